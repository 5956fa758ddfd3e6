MODULE TacTipServer
    !***********************************************************
    ! TacTip RAPID socket server for the IRB 120 (IRC5, RobotWare 6).
    !
    ! Wire protocol (the one TacTip labs already run; see
    ! docs/abb_rapid_bridge.md): TCP, big-endian. Request: uint16 command
    ! code, then float32 parameters. Reply: uint16 ack (1 ok, 0 error), then
    ! the payload; a refused command gets the ack alone. Codes:
    !   0 info            -> ASCII text, ended by a newline byte
    !   1 move joints     6 floats (deg)                  MoveAbsJ
    !   2 move linear     x,y,z (mm), qw,qx,qy,qz         MoveL
    !   3 move circular   via pose, end pose (14 floats)  MoveC
    !   4 set TCP         7 floats (tool in the flange frame)
    !   5 set work object 7 floats (object frame in the user frame)
    !   6 set speed       v_tcp (mm/s), v_ori (deg/s)
    !   7 set zone        uint16 fine flag, pzone_tcp, pzone_ori (mm), zone_ori (deg)
    !   8 get joints      -> 6 floats (deg)               CJointT
    !   9 get pose        -> 7 floats                     CRobT
    !  99 close           (no reply)
    ! Moves reply when the fine point is reached.
    !
    ! Differences from the labs' server, all invisible to its clients:
    ! - requests are framed: the code is read with \ReadNoOfBytes:=2, then
    !   exactly the parameter bytes of that code, so a request split over TCP
    !   segments is still read whole;
    ! - software limits in the robot's world frame (box, joints, speed,
    !   reachability) are checked before any motion; a refusal is a NACK;
    !   optional world zones (TacTipWorldZones.mod) stop the arm at the box;
    ! - after a lost client the server returns to listening without sending
    !   the late reply of the interrupted command to the next client;
    ! - safe defaults: v20 (20 mm/s), fine zone.
    !
    ! NOT TESTED ON A CONTROLLER: written without access to an IRC5 or
    ! RobotStudio. See docs/abb_rapid_bridge.md for what was and was not tested.
    !***********************************************************

    ! ---- cell configuration: check every value before the first run ----
    ! Port the bridge connects to (bridge parameter 'port').
    PERS num serverPort := 5000;
    ! Software workspace box of the TCP in the robot's WORLD frame (mm).
    ! The default is a cautious block in front of an IRB 120 base; set it to
    ! the stimulus plate plus a margin.
    PERS pos wsMin := [250, -250, 50];
    PERS pos wsMax := [500, 250, 350];
    ! Speed ceiling: SET_SPEED above these is refused.
    CONST num MAX_V_TCP := 100;
    CONST num MAX_V_ORI := 90;
    ! Largest zone a client may set (mm).
    CONST num MAX_ZONE := 10;
    ! IRB 120 joint ranges (deg), product specification.
    CONST num JOINT_MIN{6} := [-165, -110, -110, -160, -120, -400];
    CONST num JOINT_MAX{6} := [165, 110, 70, 160, 120, 400];
    ! Seconds to wait for the parameter bytes of a request once its code arrived.
    CONST num BODY_TIMEOUT := 2;

    CONST num ACK_ERROR := 0;
    CONST num ACK_OK := 1;

    ! Tool and work object in use; SET_TCP / SET_WORK_OBJECT change the frames.
    ! Mass and centre of gravity are those of a TacTip on its mount (about
    ! 0.25 kg, 50 mm out): measure yours (LoadIdentify) before trusting them.
    PERS tooldata tacTipTool := [TRUE, [[0, 0, 0], [1, 0, 0, 0]], [0.25, [0, 0, 50], [1, 0, 0, 0], 0, 0, 0]];
    PERS wobjdata tacTipWobj := [FALSE, TRUE, "", [[0, 0, 0], [1, 0, 0, 0]], [[0, 0, 0], [1, 0, 0, 0]]];
    VAR speeddata currentSpeed := [20, 30, 200, 15];
    VAR zonedata currentZone;
    VAR extjoint externalAxes;

    VAR socketdev serverSocket;
    VAR socketdev clientSocket;
    VAR string serverIp;
    VAR num params{14};
    VAR string refusal := "";

    PROC main()
        InitMotion;
        InitWorldZones;
        WHILE TRUE DO
            OpenServer;
            AcceptClient;
            ServeClient;
            SocketClose clientSocket;
        ENDWHILE
    ENDPROC

    PROC InitMotion()
        VAR jointtarget now;
        ConfL \Off;
        ConfJ \Off;
        currentZone := fine;
        currentSpeed := [20, 30, 200, 15];
        now := CJointT();
        externalAxes := now.extax;
    ENDPROC

    ! World zones need RobotWare option 608-1; they live in their own module
    ! so this one loads without it. Late binding skips them when absent.
    PROC InitWorldZones()
        %"TacTipDefineWorldZones"%;
    ERROR
        IF ERRNO = ERR_REFUNKPRC OR ERRNO = ERR_CALLPROC THEN
            TPWrite "TacTipServer: no world zones, software limits only";
            TRYNEXT;
        ENDIF
    ENDPROC

    PROC OpenServer()
        IF SocketGetStatus(serverSocket) = SOCKET_LISTENING THEN
            RETURN;
        ENDIF
        SocketClose serverSocket;
        serverIp := GetSysInfo(\LanIp);
        IF serverIp = "VC" THEN
            ! virtual controller in RobotStudio: serve on the PC's loopback
            serverIp := "127.0.0.1";
        ENDIF
        SocketCreate serverSocket;
        SocketBind serverSocket, serverIp, serverPort;
        SocketListen serverSocket;
        TPWrite "TacTipServer: listening on " + serverIp + ":" + NumToStr(serverPort, 0);
    ERROR
        TPWrite "TacTipServer: cannot listen (error " + NumToStr(ERRNO, 0) + "), retrying in 2 s";
        SocketClose serverSocket;
        WaitTime 2;
        RETRY;
    ENDPROC

    PROC AcceptClient()
        VAR string clientIp;
        SocketClose clientSocket;
        SocketAccept serverSocket, clientSocket \ClientAddress:=clientIp \Time:=WAIT_MAX;
        TPWrite "TacTipServer: client " + clientIp;
    ERROR
        ! the listening socket broke: make a new one and wait again
        TPWrite "TacTipServer: accept failed (error " + NumToStr(ERRNO, 0) + "), reopening";
        SocketClose serverSocket;
        OpenServer;
        RETRY;
    ENDPROC

    ! One client, one request at a time, until it closes or the socket fails.
    PROC ServeClient()
        VAR rawbytes request;
        VAR rawbytes reply;
        VAR num code;
        VAR num bodyLength;
        WHILE TRUE DO
            ClearRawBytes request;
            SocketReceive clientSocket \RawData:=request \ReadNoOfBytes:=2 \Time:=WAIT_MAX;
            UnpackRawBytes request \Network, 1, code \IntX:=UINT;
            bodyLength := BodyLength(code);
            IF code = 99 THEN
                TPWrite "TacTipServer: client closed the connection";
                RETURN;
            ENDIF
            ClearRawBytes reply;
            IF bodyLength < 0 THEN
                ! unknown code: its length is unknown too, so the stream is lost
                PackRawBytes ACK_ERROR, reply \Network, 1 \IntX:=UINT;
                SocketSend clientSocket \RawData:=reply;
                TPWrite "TacTipServer: unknown command " + NumToStr(code, 0) + ", dropping client";
                RETURN;
            ENDIF
            IF bodyLength > 0 THEN
                ClearRawBytes request;
                SocketReceive clientSocket \RawData:=request \ReadNoOfBytes:=bodyLength \Time:=BODY_TIMEOUT;
            ENDIF
            Execute code, request, reply;
            SocketSend clientSocket \RawData:=reply;
        ENDWHILE
    ERROR
        ! Lost client (closed, timed out mid-request) or any other recoverable
        ! error: drop this client and listen again. A move that was running has
        ! finished by now; its reply is never sent to the next client.
        TPWrite "TacTipServer: dropping client after error " + NumToStr(ERRNO, 0);
        RETURN;
    ENDPROC

    ! Bytes of parameters after the code; -1 for an unknown code.
    FUNC num BodyLength(num code)
        TEST code
        CASE 0, 8, 9, 99:
            RETURN 0;
        CASE 1:
            RETURN 24;
        CASE 2, 4, 5:
            RETURN 28;
        CASE 3:
            RETURN 56;
        CASE 6:
            RETURN 8;
        CASE 7:
            RETURN 14;
        DEFAULT:
            RETURN -1;
        ENDTEST
    ENDFUNC

    PROC ReadFloats(VAR rawbytes data, num first, num count)
        FOR i FROM 1 TO count DO
            UnpackRawBytes data \Network, first + 4 * (i - 1), params{i} \Float4;
        ENDFOR
    ENDPROC

    FUNC robtarget PoseFromParams(num first)
        VAR robtarget target;
        target := CRobT(\Tool:=tacTipTool \WObj:=tacTipWobj);
        target.trans := [params{first}, params{first + 1}, params{first + 2}];
        target.rot := [params{first + 3}, params{first + 4}, params{first + 5}, params{first + 6}];
        target.extax := externalAxes;
        RETURN target;
    ENDFUNC

    ! Software limits. Each returns TRUE when allowed, else sets 'refusal'.
    FUNC bool QuaternionOk(orient q)
        IF Abs(Sqrt(q.q1 * q.q1 + q.q2 * q.q2 + q.q3 * q.q3 + q.q4 * q.q4) - 1) > 0.001 THEN
            refusal := "quaternion not unit length";
            RETURN FALSE;
        ENDIF
        RETURN TRUE;
    ENDFUNC

    FUNC bool InWorkspace(pos tcpInWobj)
        VAR pos w;
        w := PoseVect(PoseMult(tacTipWobj.uframe, tacTipWobj.oframe), tcpInWobj);
        IF w.x < wsMin.x OR w.x > wsMax.x OR w.y < wsMin.y OR w.y > wsMax.y OR w.z < wsMin.z OR w.z > wsMax.z THEN
            refusal := "outside workspace box";
            RETURN FALSE;
        ENDIF
        RETURN TRUE;
    ENDFUNC

    FUNC bool Reachable(robtarget target)
        VAR jointtarget joints;
        joints := CalcJointT(target, tacTipTool \WObj:=tacTipWobj);
        RETURN JointsOk(joints);
    ERROR
        IF ERRNO = ERR_ROBLIMIT OR ERRNO = ERR_OUTSIDE_REACH THEN
            refusal := "not reachable";
            RETURN FALSE;
        ENDIF
    ENDFUNC

    FUNC num Axis(jointtarget j, num i)
        TEST i
        CASE 1:
            RETURN j.robax.rax_1;
        CASE 2:
            RETURN j.robax.rax_2;
        CASE 3:
            RETURN j.robax.rax_3;
        CASE 4:
            RETURN j.robax.rax_4;
        CASE 5:
            RETURN j.robax.rax_5;
        DEFAULT:
            RETURN j.robax.rax_6;
        ENDTEST
    ENDFUNC

    FUNC bool JointsOk(jointtarget j)
        FOR i FROM 1 TO 6 DO
            IF Axis(j, i) < JOINT_MIN{i} OR Axis(j, i) > JOINT_MAX{i} THEN
                refusal := "joint " + NumToStr(i, 0) + " out of range";
                RETURN FALSE;
            ENDIF
        ENDFOR
        RETURN TRUE;
    ENDFUNC

    FUNC bool TargetOk(robtarget target)
        RETURN QuaternionOk(target.rot) AND InWorkspace(target.trans) AND Reachable(target);
    ENDFUNC

    ! Run one command; fill 'reply' (ack, then payload when ok).
    PROC Execute(num code, VAR rawbytes request, VAR rawbytes reply)
        VAR bool ok := TRUE;
        VAR robtarget target;
        VAR robtarget via;
        VAR jointtarget joints;
        VAR num fineFlag;
        refusal := "";
        TEST code
        CASE 0:
            PackRawBytes ACK_OK, reply \Network, 1 \IntX:=UINT;
            PackRawBytes "TacTipServer 1.0, " + GetSysInfo(\RobotType) + ", ", reply, RawBytesLen(reply) + 1 \ASCII;
            PackRawBytes GetSysInfo(\SerialNo) + ", RW " + GetSysInfo(\SWVersion), reply, RawBytesLen(reply) + 1 \ASCII;
            PackRawBytes 10, reply, RawBytesLen(reply) + 1 \IntX:=USINT;
            RETURN;
        CASE 1:
            ReadFloats request, 1, 6;
            joints := [[params{1}, params{2}, params{3}, params{4}, params{5}, params{6}], externalAxes];
            ok := JointsOk(joints);
            IF ok THEN
                target := CalcRobT(joints, tacTipTool \WObj:=tacTipWobj);
                ok := InWorkspace(target.trans);
            ENDIF
            IF ok THEN
                MoveAbsJ joints, currentSpeed, currentZone, tacTipTool \WObj:=tacTipWobj;
            ENDIF
        CASE 2:
            ReadFloats request, 1, 7;
            target := PoseFromParams(1);
            ok := TargetOk(target);
            IF ok THEN
                MoveL target, currentSpeed, currentZone, tacTipTool \WObj:=tacTipWobj;
            ENDIF
        CASE 3:
            ! Only the via and end points are checked; the arc between them is
            ! covered by the world zones when TacTipWorldZones.mod is loaded.
            ReadFloats request, 1, 14;
            via := PoseFromParams(1);
            target := PoseFromParams(8);
            ok := TargetOk(via) AND TargetOk(target);
            IF ok THEN
                MoveC via, target, currentSpeed, currentZone, tacTipTool \WObj:=tacTipWobj;
            ENDIF
        CASE 4:
            ReadFloats request, 1, 7;
            ok := QuaternionOk([params{4}, params{5}, params{6}, params{7}]);
            IF ok THEN
                tacTipTool.tframe.trans := [params{1}, params{2}, params{3}];
                tacTipTool.tframe.rot := [params{4}, params{5}, params{6}, params{7}];
            ENDIF
        CASE 5:
            ReadFloats request, 1, 7;
            ok := QuaternionOk([params{4}, params{5}, params{6}, params{7}]);
            IF ok THEN
                tacTipWobj.oframe.trans := [params{1}, params{2}, params{3}];
                tacTipWobj.oframe.rot := [params{4}, params{5}, params{6}, params{7}];
            ENDIF
        CASE 6:
            ReadFloats request, 1, 2;
            IF params{1} <= 0 OR params{1} > MAX_V_TCP OR params{2} <= 0 OR params{2} > MAX_V_ORI THEN
                ok := FALSE;
                refusal := "speed out of range";
            ELSE
                currentSpeed.v_tcp := params{1};
                currentSpeed.v_ori := params{2};
            ENDIF
        CASE 7:
            UnpackRawBytes request \Network, 1, fineFlag \IntX:=UINT;
            UnpackRawBytes request \Network, 3, params{1} \Float4;
            UnpackRawBytes request \Network, 7, params{2} \Float4;
            UnpackRawBytes request \Network, 11, params{3} \Float4;
            IF fineFlag = 1 THEN
                currentZone := fine;
            ELSEIF params{1} < 0 OR params{1} > MAX_ZONE OR params{2} < 0 OR params{2} > MAX_ZONE
                    OR params{3} < 0 OR params{3} > MAX_ZONE THEN
                ok := FALSE;
                refusal := "zone out of range";
            ELSE
                currentZone := [FALSE, params{1}, params{2}, params{2}, params{3}, params{2}, params{3}];
            ENDIF
        CASE 8:
            joints := CJointT();
            PackRawBytes ACK_OK, reply \Network, 1 \IntX:=UINT;
            PackRawBytes joints.robax.rax_1, reply \Network, RawBytesLen(reply) + 1 \Float4;
            PackRawBytes joints.robax.rax_2, reply \Network, RawBytesLen(reply) + 1 \Float4;
            PackRawBytes joints.robax.rax_3, reply \Network, RawBytesLen(reply) + 1 \Float4;
            PackRawBytes joints.robax.rax_4, reply \Network, RawBytesLen(reply) + 1 \Float4;
            PackRawBytes joints.robax.rax_5, reply \Network, RawBytesLen(reply) + 1 \Float4;
            PackRawBytes joints.robax.rax_6, reply \Network, RawBytesLen(reply) + 1 \Float4;
            RETURN;
        CASE 9:
            target := CRobT(\Tool:=tacTipTool \WObj:=tacTipWobj);
            PackRawBytes ACK_OK, reply \Network, 1 \IntX:=UINT;
            PackRawBytes target.trans.x, reply \Network, RawBytesLen(reply) + 1 \Float4;
            PackRawBytes target.trans.y, reply \Network, RawBytesLen(reply) + 1 \Float4;
            PackRawBytes target.trans.z, reply \Network, RawBytesLen(reply) + 1 \Float4;
            PackRawBytes target.rot.q1, reply \Network, RawBytesLen(reply) + 1 \Float4;
            PackRawBytes target.rot.q2, reply \Network, RawBytesLen(reply) + 1 \Float4;
            PackRawBytes target.rot.q3, reply \Network, RawBytesLen(reply) + 1 \Float4;
            PackRawBytes target.rot.q4, reply \Network, RawBytesLen(reply) + 1 \Float4;
            RETURN;
        ENDTEST
        IF ok THEN
            PackRawBytes ACK_OK, reply \Network, 1 \IntX:=UINT;
        ELSE
            TPWrite "TacTipServer: refused command " + NumToStr(code, 0) + ": " + refusal;
            PackRawBytes ACK_ERROR, reply \Network, 1 \IntX:=UINT;
        ENDIF
    ENDPROC
ENDMODULE
